//! Deformation-aware interpolation between two slices (docs/method.md §5, "warp"): a smooth 2D
//! displacement field that carries one slice's water surface onto the other's, and the blend
//! of the two distance fields each moved part of the way along it.
//!
//! # Registration
//! [`register`] estimates u(p) such that φ_a(p − u/2) ≈ φ_b(p + u/2) near the surfaces: the
//! symmetric form of brightness constancy, so that the half-way field is what both slices
//! agree on. It is variational optical flow (Horn & Schunck 1981, "Determining optical flow")
//! made coarse to fine with repeated warping (Brox et al. 2004, "High accuracy optical flow
//! estimation based on a theory for warping"), the approach Thuerey et al. (TOG 2017,
//! "Interpolations of smoke and liquid simulations") follow for liquid distance fields:
//!
//! ```text
//! E(u) = Σ_p ω(p) (φ_b(p + u/2) − φ_a(p − u/2))² + λ² Σ_p |∇u(p)|²
//! ```
//!
//! linearised about the current u at each warp and minimised by red-black Gauss–Seidel. The
//! data weight ω = 1 / (1 + (m / 2)²), m = min(|φ_a|, |φ_b|) in cells of the level, keeps the
//! fit on the narrow band, where the surfaces are. A distance field has a unit gradient
//! almost everywhere, so the data term pins the motion normal to the surface and the
//! smoothness term carries it along the surface (the aperture problem).
//!
//! The stored fields are clamped to ± band cells ([`crate::field::sdf`]), which would leave a
//! motion larger than the band with nothing to follow: before registering, each field is
//! extended beyond its band by a chamfer distance (3 × 3 mask, steps 1 and √2), keeping every
//! value inside the band and every sign.
//!
//! # Blend
//! [`blend`] evaluates, at fraction w from slice a to slice b,
//!
//! ```text
//! φ(p; w) = (1 − w) φ_a(p − w u(p)) + w φ_b(p + (1 − w) u(p))
//! ```
//!
//! with bilinear sampling of the stored (clamped) fields. At w = 0 it is φ_a and at w = 1
//! φ_b, sample for sample; with u = 0 it is the linear blend.

use crate::field::Grid2;

/// Version of the registration and blend: part of the canonical form of a `mesh` that warps
/// ([`super::Interpolation`]), so changing either recomputes exactly the warped meshes.
pub const VERSION: u32 = 2;

/// The coarsest level's smaller side is at least this many samples.
const MIN_LEVEL_SIDE: usize = 6;
/// At most this many levels (the finest included).
const MAX_LEVELS: usize = 6;
/// Linearisations per level.
const WARPS: usize = 2;
/// Gauss–Seidel sweeps per linearisation.
const SWEEPS: usize = 6;
/// Samples farther than this from both surfaces (in cells of the level) are not fitted.
const ACTIVE: f32 = 8.0;
/// Over-relaxation of the sweeps.
const SOR: f32 = 1.6;

/// Parameters of the registration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WarpParams {
    /// λ: the smoothness weight, in cells (larger: smoother, stiffer displacements).
    pub smoothness: f64,
}

impl Default for WarpParams {
    fn default() -> Self {
        WarpParams { smoothness: 2.0 }
    }
}

/// A displacement field on a grid, in cells of that grid, [`Grid2::index`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct Flow {
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// x displacement (cells).
    pub u: Vec<f32>,
    /// y displacement (cells).
    pub v: Vec<f32>,
}

impl Flow {
    /// No displacement.
    pub fn zero(nx: usize, ny: usize) -> Flow {
        Flow {
            nx,
            ny,
            u: vec![0.0; nx * ny],
            v: vec![0.0; nx * ny],
        }
    }

    /// True when every displacement is zero.
    pub fn is_zero(&self) -> bool {
        self.u.iter().chain(&self.v).all(|&x| x == 0.0)
    }
}

/// A scalar image of one pyramid level, in cells of that level.
#[derive(Clone)]
struct Image {
    nx: usize,
    ny: usize,
    data: Vec<f32>,
}

impl Image {
    #[inline]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[j * self.nx + i]
    }

    /// Bilinear sample at (x, y) in samples, clamped to the image.
    #[inline]
    fn sample(&self, x: f32, y: f32) -> f32 {
        let xm = (self.nx - 1) as f32;
        let ym = (self.ny - 1) as f32;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        // Non-negative after the clamp: truncation is the floor.
        let (i0, j0) = (x as usize, y as usize);
        let (i1, j1) = ((i0 + 1).min(self.nx - 1), (j0 + 1).min(self.ny - 1));
        let (fx, fy) = (x - i0 as f32, y - j0 as f32);
        let a = self.at(i0, j0) + (self.at(i1, j0) - self.at(i0, j0)) * fx;
        let b = self.at(i0, j1) + (self.at(i1, j1) - self.at(i0, j1)) * fx;
        a + (b - a) * fy
    }

    /// Half the size: each sample the mean of a 2 × 2 block (edge samples repeated), in cells
    /// of the new level (values halved).
    fn down(&self) -> Image {
        let (nx, ny) = (self.nx.div_ceil(2), self.ny.div_ceil(2));
        let mut data = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            let (j0, j1) = (2 * j, (2 * j + 1).min(self.ny - 1));
            for i in 0..nx {
                let (i0, i1) = (2 * i, (2 * i + 1).min(self.nx - 1));
                let s = self.at(i0, j0) + self.at(i1, j0) + self.at(i0, j1) + self.at(i1, j1);
                data.push(s * 0.125);
            }
        }
        Image { nx, ny, data }
    }

    /// Central differences (one-sided at the border), per sample.
    fn gradient(&self) -> (Image, Image) {
        let (nx, ny) = (self.nx, self.ny);
        let mut gx = vec![0.0; nx * ny];
        let mut gy = vec![0.0; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let (l, r) = (i.saturating_sub(1), (i + 1).min(nx - 1));
                let (d, u) = (j.saturating_sub(1), (j + 1).min(ny - 1));
                if r > l {
                    gx[j * nx + i] = (self.at(r, j) - self.at(l, j)) / (r - l) as f32;
                }
                if u > d {
                    gy[j * nx + i] = (self.at(i, u) - self.at(i, d)) / (u - d) as f32;
                }
            }
        }
        (Image { nx, ny, data: gx }, Image { nx, ny, data: gy })
    }
}

/// The field in cells, extended beyond its clamped band by a chamfer distance (module
/// header). `phi` is in world units; samples at the clamp value (the largest magnitude, when
/// some sample is below it) are the ones extended.
fn extended(grid: &Grid2, phi: &[f32]) -> Image {
    let (nx, ny) = (grid.nx, grid.ny);
    let inv = (1.0 / grid.cell) as f32;
    let clamp = phi.iter().fold(0f32, |m, v| m.max(v.abs()));
    let known = |v: f32| v.abs() < clamp * (1.0 - 1e-6);
    let mut d: Vec<f32> = phi
        .iter()
        .map(|&v| {
            if known(v) {
                v.abs() * inv
            } else {
                f32::INFINITY
            }
        })
        .collect();
    if d.iter().all(|x| x.is_infinite()) {
        // No surface (all air or all water): the field stays as it is.
        return Image {
            nx,
            ny,
            data: phi.iter().map(|&v| v * inv).collect(),
        };
    }
    let diag = std::f32::consts::SQRT_2;
    // Forward pass (from the lower-left), then backward.
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            let mut m = d[k];
            if i > 0 {
                m = m.min(d[k - 1] + 1.0);
            }
            if j > 0 {
                m = m.min(d[k - nx] + 1.0);
                if i > 0 {
                    m = m.min(d[k - nx - 1] + diag);
                }
                if i + 1 < nx {
                    m = m.min(d[k - nx + 1] + diag);
                }
            }
            d[k] = m;
        }
    }
    for j in (0..ny).rev() {
        for i in (0..nx).rev() {
            let k = j * nx + i;
            let mut m = d[k];
            if i + 1 < nx {
                m = m.min(d[k + 1] + 1.0);
            }
            if j + 1 < ny {
                m = m.min(d[k + nx] + 1.0);
                if i + 1 < nx {
                    m = m.min(d[k + nx + 1] + diag);
                }
                if i > 0 {
                    m = m.min(d[k + nx - 1] + diag);
                }
            }
            d[k] = m;
        }
    }
    let data = phi
        .iter()
        .zip(&d)
        .map(|(&v, &m)| if v >= 0.0 { m } else { -m })
        .collect();
    Image { nx, ny, data }
}

/// The displacement u that carries `a`'s surface onto `b`'s (module header), in cells of
/// `grid`. Identical fields give u = 0 exactly. `a` and `b` are distance fields on `grid`
/// (world units, positive in water).
pub fn register(grid: &Grid2, a: &[f32], b: &[f32], params: &WarpParams) -> Flow {
    let (nx, ny) = (grid.nx, grid.ny);
    if a == b || nx < 2 || ny < 2 {
        return Flow::zero(nx, ny);
    }
    let mut pa = vec![extended(grid, a)];
    let mut pb = vec![extended(grid, b)];
    while pa.len() < MAX_LEVELS {
        let last = pa.last().expect("one level");
        if last.nx.min(last.ny) / 2 < MIN_LEVEL_SIDE {
            break;
        }
        let (da, db) = (last.down(), pb.last().expect("one level").down());
        pa.push(da);
        pb.push(db);
    }
    let lambda2 = (params.smoothness * params.smoothness) as f32;
    let mut flow: Option<Flow> = None;
    for level in (0..pa.len()).rev() {
        let (ia, ib) = (&pa[level], &pb[level]);
        let mut f = match flow {
            None => Flow::zero(ia.nx, ia.ny),
            Some(c) => up(&c, ia.nx, ia.ny),
        };
        refine(ia, ib, &mut f, lambda2);
        flow = Some(f);
    }
    let mut f = flow.expect("at least one level");
    // Rounded to 1/64 cell (far below what the fit resolves), so that a stored flow
    // ([`encode`]) is the computed one bit for bit.
    for x in f.u.iter_mut().chain(f.v.iter_mut()) {
        *x = (x.clamp(-QUANT_LIMIT, QUANT_LIMIT) * 64.0).round() / 64.0;
    }
    f
}

/// Largest displacement a flow holds, in cells: what 16 bits hold at 1/64 cell.
const QUANT_LIMIT: f32 = 511.0;

/// A flow as bytes: its size, then each component's samples in 1/64 cells as 16-bit
/// differences along the rows (smooth flows compress well so).
pub fn encode(f: &Flow) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + 4 * f.u.len());
    out.extend_from_slice(&(f.nx as u32).to_le_bytes());
    out.extend_from_slice(&(f.ny as u32).to_le_bytes());
    for c in [&f.u, &f.v] {
        let mut prev = 0i16;
        for (k, &x) in c.iter().enumerate() {
            if f.nx > 0 && k % f.nx == 0 {
                prev = 0;
            }
            // |x| ≤ QUANT_LIMIT, so x · 64 fits 16 bits; differences wrap and unwrap exactly.
            let q = (x * 64.0).round() as i16;
            out.extend_from_slice(&q.wrapping_sub(prev).to_le_bytes());
            prev = q;
        }
    }
    out
}

/// The flow [`encode`] wrote, if `bytes` are one of `nx` × `ny`.
pub fn decode(bytes: &[u8], nx: usize, ny: usize) -> Option<Flow> {
    let n = nx * ny;
    if bytes.len() != 8 + 4 * n
        || u32::from_le_bytes(bytes[0..4].try_into().ok()?) as usize != nx
        || u32::from_le_bytes(bytes[4..8].try_into().ok()?) as usize != ny
    {
        return None;
    }
    let mut comps = [Vec::with_capacity(n), Vec::with_capacity(n)];
    for (c, comp) in comps.iter_mut().enumerate() {
        let mut prev = 0i16;
        for k in 0..n {
            if k % nx == 0 {
                prev = 0;
            }
            let at = 8 + 2 * (c * n + k);
            prev = prev.wrapping_add(i16::from_le_bytes([bytes[at], bytes[at + 1]]));
            comp.push(prev as f32 / 64.0);
        }
    }
    let [u, v] = comps;
    Some(Flow { nx, ny, u, v })
}

/// Bytes of flows [`register_memo`] keeps.
const MEMO_BYTES: usize = 96 << 20;

/// Registrations made in this process, by a digest of their inputs, least recently used
/// dropped first.
struct Memo {
    flows: std::collections::HashMap<[u8; 32], (std::sync::Arc<Flow>, u64)>,
    bytes: usize,
    tick: u64,
}

static MEMO: std::sync::Mutex<Option<Memo>> = std::sync::Mutex::new(None);

/// What a flow counts against [`MEMO_BYTES`]: its two components and a little for the entry.
fn memo_bytes(f: &Flow) -> usize {
    8 * f.u.len() + 64
}

/// [`register`], remembered: every variant, frame and edit of this process that puts the
/// same two fields side by side (the same two members at the same two frames) reuses the
/// flow. A pure function's memo, so results do not depend on what it holds.
///
/// Beyond the process, `aux` (the cache, for the engine's nodes) keeps them across runs:
/// a flow found there is used as it is ([`decode`] of what [`encode`] wrote, the computed
/// flow bit for bit), and one computed here is stored there.
pub fn register_memo(
    grid: &Grid2,
    a: &[f32],
    b: &[f32],
    params: &WarpParams,
    aux: &dyn crate::node::AuxStore,
) -> std::sync::Arc<Flow> {
    let key = {
        let mut h = blake3::Hasher::new();
        h.update(&VERSION.to_le_bytes());
        for v in [grid.nx as u64, grid.ny as u64, grid.cell.to_bits()] {
            h.update(&v.to_le_bytes());
        }
        h.update(&params.smoothness.to_bits().to_le_bytes());
        let mut bytes = Vec::with_capacity(4 * (a.len() + b.len()) + 16);
        for f in [a, b] {
            bytes.extend_from_slice(&(f.len() as u64).to_le_bytes());
            bytes.extend(f.iter().flat_map(|v| v.to_bits().to_le_bytes()));
        }
        h.update(&bytes);
        *h.finalize().as_bytes()
    };
    {
        let mut m = MEMO.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(memo) = m.as_mut() {
            memo.tick += 1;
            let tick = memo.tick;
            if let Some((f, used)) = memo.flows.get_mut(&key) {
                *used = tick;
                return f.clone();
            }
        }
    }
    let stored = aux.get(&key).and_then(|b| decode(&b, grid.nx, grid.ny));
    let flow = std::sync::Arc::new(match stored {
        Some(f) => f,
        None => {
            let f = register(grid, a, b, params);
            aux.put(&key, &encode(&f));
            f
        }
    });
    let size = memo_bytes(&flow);
    let mut m = MEMO.lock().unwrap_or_else(|e| e.into_inner());
    let memo = m.get_or_insert_with(|| Memo {
        flows: Default::default(),
        bytes: 0,
        tick: 0,
    });
    while memo.bytes + size > MEMO_BYTES && !memo.flows.is_empty() {
        let oldest = *memo
            .flows
            .iter()
            .min_by_key(|(_, (_, used))| *used)
            .map(|(k, _)| k)
            .expect("not empty");
        if let Some((f, _)) = memo.flows.remove(&oldest) {
            memo.bytes -= memo_bytes(&f);
        }
    }
    memo.tick += 1;
    let tick = memo.tick;
    if memo.flows.insert(key, (flow.clone(), tick)).is_none() {
        memo.bytes += size;
    }
    flow
}

/// The coarser level's flow on a grid of `nx` × `ny`: fine sample i sits at coarse
/// coordinate (i − 1/2) / 2 ([`Image::down`]'s blocks), displacements doubled.
fn up(c: &Flow, nx: usize, ny: usize) -> Flow {
    let cu = Image {
        nx: c.nx,
        ny: c.ny,
        data: c.u.clone(),
    };
    let cv = Image {
        nx: c.nx,
        ny: c.ny,
        data: c.v.clone(),
    };
    let mut f = Flow::zero(nx, ny);
    for j in 0..ny {
        let y = (j as f32 - 0.5) * 0.5;
        for i in 0..nx {
            let x = (i as f32 - 0.5) * 0.5;
            f.u[j * nx + i] = 2.0 * cu.sample(x, y);
            f.v[j * nx + i] = 2.0 * cv.sample(x, y);
        }
    }
    f
}

/// [`WARPS`] linearisations of the energy about the current flow, each minimised by
/// [`SWEEPS`] red-black over-relaxed Gauss–Seidel sweeps (the order makes the result
/// independent of anything but the inputs).
fn refine(a: &Image, b: &Image, f: &mut Flow, lambda2: f32) {
    let (nx, ny) = (a.nx, a.ny);
    let n = nx * ny;
    let (gax, gay) = a.gradient();
    let (gbx, gby) = b.gradient();
    // Per sample: weighted gradient terms of the linearised data term.
    let mut gx = vec![0f32; n];
    let mut gy = vec![0f32; n];
    let mut w = vec![0f32; n];
    let mut r = vec![0f32; n];
    // Only samples near a surface are fitted; the rest keep the coarser level's flow, which
    // the blend never reads where it matters.
    let active: Vec<bool> = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| x.abs().min(y.abs()) <= ACTIVE)
        .collect();
    for _ in 0..WARPS {
        for j in 0..ny {
            for i in 0..nx {
                let k = j * nx + i;
                if !active[k] {
                    continue;
                }
                let (hu, hv) = (0.5 * f.u[k], 0.5 * f.v[k]);
                let (xa, ya) = (i as f32 - hu, j as f32 - hv);
                let (xb, yb) = (i as f32 + hu, j as f32 + hv);
                let va = a.sample(xa, ya);
                let vb = b.sample(xb, yb);
                let m = va.abs().min(vb.abs());
                w[k] = 1.0 / (1.0 + 0.25 * m * m);
                gx[k] = 0.5 * (gax.sample(xa, ya) + gbx.sample(xb, yb));
                gy[k] = 0.5 * (gay.sample(xa, ya) + gby.sample(xb, yb));
                // Residual at the current flow, minus what the linear term already holds:
                // the data term reads r + g · (u_new − u_now).
                r[k] = vb - va - (gx[k] * f.u[k] + gy[k] * f.v[k]);
            }
        }
        for _ in 0..SWEEPS {
            for colour in 0..2 {
                for j in 0..ny {
                    let start = (j + colour) % 2;
                    for i in (start..nx).step_by(2) {
                        let k = j * nx + i;
                        if !active[k] {
                            continue;
                        }
                        let (mut su, mut sv, mut c) = (0f32, 0f32, 0f32);
                        if i > 0 {
                            su += f.u[k - 1];
                            sv += f.v[k - 1];
                            c += 1.0;
                        }
                        if i + 1 < nx {
                            su += f.u[k + 1];
                            sv += f.v[k + 1];
                            c += 1.0;
                        }
                        if j > 0 {
                            su += f.u[k - nx];
                            sv += f.v[k - nx];
                            c += 1.0;
                        }
                        if j + 1 < ny {
                            su += f.u[k + nx];
                            sv += f.v[k + nx];
                            c += 1.0;
                        }
                        // Minimise w (r + g·u)² + λ² Σ_neighbours (u − u_n)² over u at k:
                        // (w g gᵀ + λ² c I) u = λ² s − w r g, solved in closed form.
                        let (wk, gxk, gyk, rk) = (w[k], gx[k], gy[k], r[k]);
                        let l = lambda2 * c;
                        let (bu, bv) = (lambda2 * su - wk * rk * gxk, lambda2 * sv - wk * rk * gyk);
                        // (l I + w g gᵀ)⁻¹ = (I − w g gᵀ / (l + w |g|²)) / l.
                        let gg = wk * (gxk * gxk + gyk * gyk);
                        let proj = wk * (gxk * bu + gyk * bv) / (l + gg);
                        let nu = (bu - proj * gxk) / l;
                        let nv = (bv - proj * gyk) / l;
                        f.u[k] += SOR * (nu - f.u[k]);
                        f.v[k] += SOR * (nv - f.v[k]);
                    }
                }
            }
        }
    }
}

/// Bilinear sample of a world-unit field on `grid` at (x, y) in samples, clamped to the grid.
#[inline]
pub fn sample(grid: &Grid2, phi: &[f32], x: f64, y: f64) -> f64 {
    let (nx, ny) = (grid.nx, grid.ny);
    let x = x.clamp(0.0, (nx - 1) as f64);
    let y = y.clamp(0.0, (ny - 1) as f64);
    // Non-negative after the clamp: truncation is the floor.
    let (i0, j0) = (x as usize, y as usize);
    let (i1, j1) = ((i0 + 1).min(nx - 1), (j0 + 1).min(ny - 1));
    let (fx, fy) = (x - i0 as f64, y - j0 as f64);
    let at = |i: usize, j: usize| phi[j * nx + i] as f64;
    if fx == 0.0 && fy == 0.0 {
        return at(i0, j0);
    }
    let lo = at(i0, j0) + (at(i1, j0) - at(i0, j0)) * fx;
    let hi = at(i0, j1) + (at(i1, j1) - at(i0, j1)) * fx;
    lo + (hi - lo) * fy
}

/// φ(p; w) of the module header into `out` (`grid.len()` values): `a` moved w of the way
/// along `flow`, `b` moved the rest, blended with weights 1 − w and w. At w = 0 this is `a`
/// and at w = 1 `b`, exactly.
pub fn blend(grid: &Grid2, a: &[f32], b: &[f32], flow: &Flow, w: f64, out: &mut [f32]) {
    if w <= 0.0 {
        out.copy_from_slice(a);
        return;
    }
    if w >= 1.0 {
        out.copy_from_slice(b);
        return;
    }
    let nx = grid.nx;
    for (k, o) in out.iter_mut().enumerate() {
        let (i, j) = ((k % nx) as f64, (k / nx) as f64);
        let (u, v) = (flow.u[k] as f64, flow.v[k] as f64);
        let va = sample(grid, a, i - w * u, j - w * v);
        let vb = sample(grid, b, i + (1.0 - w) * u, j + (1.0 - w) * v);
        *o = ((1.0 - w) * va + w * vb) as f32;
    }
}

/// The C1 form of [`blend`] (`z_blend = "cubic"` with the warp): a point's path from slice
/// `a` to slice `b` is the cubic Hermite curve H(t) with H(0) = 0, H(1) = u and the tangents
/// at the ends the mean of the flows on either side of that slice (Catmull–Rom; at the
/// stack's end slices the flow itself), and the two moved fields are weighted by the
/// smoothstep s(t) = t²(3 − 2t):
///
/// φ(p; t) = (1 − s) φ_a(p − H(t)) + s φ_b(p + u − H(t)).
///
/// At a slice both neighbouring intervals give the slice's field, and the derivative in t
/// is −∇φ · m there from both sides (s′ = 0 at the ends, and both paths have the slice's
/// tangent m), so the field is C1 across slice planes where [`blend`] is only C0. `before`
/// is the flow of the interval before (into `a`), `after` of the one after (out of `b`),
/// each with w = this interval's length in z over the two intervals' together: the tangent
/// is the secant over both intervals, w (u_neighbour + u), in units of this interval (a flow
/// is a displacement per interval). On evenly spaced slices w = 1/2, the mean of the two
/// flows (Catmull–Rom); unevenly spaced (members passed through between slices) the slope in
/// z still matches on both sides, and a very short interval next to a long one keeps the
/// tangent within the two flows' sum. At t = 0 this is `a` and at t = 1 `b`, exactly; with
/// every flow zero it is the smoothstep blend of the two fields.
#[allow(clippy::too_many_arguments)]
pub fn blend_c1(
    grid: &Grid2,
    a: &[f32],
    b: &[f32],
    flow: &Flow,
    before: Option<(&Flow, f64)>,
    after: Option<(&Flow, f64)>,
    t: f64,
    out: &mut [f32],
) {
    if t <= 0.0 {
        out.copy_from_slice(a);
        return;
    }
    if t >= 1.0 {
        out.copy_from_slice(b);
        return;
    }
    let nx = grid.nx;
    // Hermite basis for the start tangent, the end value and the end tangent.
    let (h10, h01, h11) = (
        t * (1.0 - t) * (1.0 - t),
        t * t * (3.0 - 2.0 * t),
        t * t * (t - 1.0),
    );
    let s = h01;
    let mean = |f: Option<(&Flow, f64)>, k: usize, own: (f64, f64)| match f {
        Some((f, w)) => ((f.u[k] as f64 + own.0) * w, (f.v[k] as f64 + own.1) * w),
        None => own,
    };
    for (k, o) in out.iter_mut().enumerate() {
        let (i, j) = ((k % nx) as f64, (k / nx) as f64);
        let u = (flow.u[k] as f64, flow.v[k] as f64);
        let (m0, m1) = (mean(before, k, u), mean(after, k, u));
        let h = (
            h10 * m0.0 + h01 * u.0 + h11 * m1.0,
            h10 * m0.1 + h01 * u.1 + h11 * m1.1,
        );
        let va = sample(grid, a, i - h.0, j - h.1);
        let vb = sample(grid, b, i + u.0 - h.0, j + u.1 - h.1);
        *o = ((1.0 - s) * va + s * vb) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far `phi`'s surface lies from `truth`'s, near the truth's surface: the mean and the
    /// largest |φ − truth| over samples within a cell of it (both are distance fields, so this
    /// is the distance between the surfaces there), in metres; and the water area's relative
    /// error.
    struct Off {
        mean: f64,
        max: f64,
        area_rel: f64,
    }

    fn off(g: &Grid2, phi: &[f32], truth: &[f32]) -> Off {
        let (mut s, mut n, mut max) = (0.0, 0.0, 0f64);
        for k in 0..g.len() {
            if (truth[k] as f64).abs() < g.cell {
                let d = (phi[k] as f64 - truth[k] as f64).abs();
                s += d;
                n += 1.0;
                max = max.max(d);
            }
        }
        let wet = |f: &[f32]| f.iter().filter(|&&v| v > 0.0).count() as f64;
        Off {
            mean: s / n,
            max,
            area_rel: wet(phi) / wet(truth) - 1.0,
        }
    }

    fn linear(a: &[f32], b: &[f32], w: f64) -> Vec<f32> {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| ((1.0 - w) * x as f64 + w * y as f64) as f32)
            .collect()
    }

    fn grid(nx: usize, ny: usize) -> Grid2 {
        Grid2 {
            origin: [0.0, 0.0],
            cell: 0.01,
            nx,
            ny,
        }
    }

    /// A disc of water, clamped to ± `band` cells as the `sdf` stage stores it.
    fn disc(g: &Grid2, c: [f64; 2], r: f64, band: f64) -> Vec<f32> {
        let lim = band * g.cell;
        (0..g.len())
            .map(|k| {
                let (x, y) = (g.x(k % g.nx), g.y(k / g.nx));
                let d = r - ((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt();
                d.clamp(-lim, lim) as f32
            })
            .collect()
    }

    /// The flow's mean over samples within a cell of `phi`'s surface.
    fn mean_near_surface(g: &Grid2, phi: &[f32], f: &Flow) -> [f64; 2] {
        let (mut s, mut n) = ([0.0; 2], 0.0);
        for k in 0..g.len() {
            if (phi[k] as f64).abs() < g.cell {
                s[0] += f.u[k] as f64;
                s[1] += f.v[k] as f64;
                n += 1.0;
            }
        }
        [s[0] / n, s[1] / n]
    }

    #[test]
    fn a_stored_flow_is_the_computed_one_bit_for_bit() {
        let g = grid(60, 40);
        let a = disc(&g, [0.25, 0.2], 0.1, 4.0);
        let b = disc(&g, [0.33, 0.22], 0.09, 4.0);
        let f = register(&g, &a, &b, &WarpParams::default());
        assert_eq!(decode(&encode(&f), g.nx, g.ny), Some(f.clone()));
        // The extremes a flow may hold, next to each other: the row differences wrap.
        let mut big = Flow::zero(3, 2);
        big.u = vec![QUANT_LIMIT, -QUANT_LIMIT, QUANT_LIMIT, 0.015625, -0.5, 1.0];
        assert_eq!(decode(&encode(&big), 3, 2), Some(big.clone()));
        // Bytes of another size or grid are not a flow.
        assert_eq!(decode(&encode(&big), 2, 3), None);
        assert_eq!(decode(&encode(&big)[1..], 3, 2), None);
        // The memo reads a stored flow and stores a computed one.
        struct One(std::sync::Mutex<Option<Vec<u8>>>);
        impl crate::node::AuxStore for One {
            fn get(&self, _: &[u8; 32]) -> Option<Vec<u8>> {
                self.0.lock().unwrap().clone()
            }
            fn put(&self, _: &[u8; 32], raw: &[u8]) {
                *self.0.lock().unwrap() = Some(raw.to_vec());
            }
        }
        let store = One(std::sync::Mutex::new(None));
        let c = disc(&g, [0.3, 0.19], 0.1, 4.0);
        let computed = register_memo(&g, &a, &c, &WarpParams::default(), &store);
        assert_eq!(
            store.0.lock().unwrap().as_deref(),
            Some(&encode(&computed)[..])
        );
    }

    #[test]
    fn identical_fields_give_no_displacement_and_the_linear_blend() {
        let g = grid(60, 40);
        let a = disc(&g, [0.3, 0.2], 0.1, 4.0);
        let f = register(&g, &a, &a, &WarpParams::default());
        assert!(f.is_zero());
        let mut out = vec![0.0; g.len()];
        for w in [0.0, 0.25, 0.5, 1.0] {
            blend(&g, &a, &a, &f, w, &mut out);
            assert_eq!(out, a, "w = {w}");
        }
    }

    #[test]
    fn the_blend_is_each_slice_at_its_end() {
        let g = grid(60, 40);
        let a = disc(&g, [0.25, 0.2], 0.1, 4.0);
        let b = disc(&g, [0.33, 0.22], 0.09, 4.0);
        let f = register(&g, &a, &b, &WarpParams::default());
        assert!(!f.is_zero());
        let mut out = vec![0.0; g.len()];
        blend(&g, &a, &b, &f, 0.0, &mut out);
        assert_eq!(out, a);
        blend(&g, &a, &b, &f, 1.0, &mut out);
        assert_eq!(out, b);
        // Just inside the ends: within rounding of a sample lookup away.
        blend(&g, &a, &b, &f, 1e-12, &mut out);
        assert!(out.iter().zip(&a).all(|(x, y)| (x - y).abs() < 1e-6));
    }

    /// Water behind plane fronts at these x (positive inside), exact.
    fn plane_fronts(g: &Grid2, fronts: &[f64]) -> Vec<Vec<f32>> {
        fronts
            .iter()
            .map(|&f| (0..g.len()).map(|k| (f - g.x(k % g.nx)) as f32).collect())
            .collect()
    }

    /// A flow of `cells` along x everywhere.
    fn uniform_flow(g: &Grid2, cells: f32) -> Flow {
        Flow {
            u: vec![cells; g.len()],
            v: vec![0.0; g.len()],
            ..Flow::zero(g.nx, g.ny)
        }
    }

    /// A plane front moving 6 cells, then 10: the warped blend's slope in z jumps at the
    /// middle slice by the change of flow, the C1 blend's does not; both give the slices at
    /// their ends, and identical fields with no flow give the field itself.
    #[test]
    fn the_c1_blend_has_no_crease_at_a_slice() {
        let g = grid(80, 10);
        let fields = plane_fronts(&g, &[0.2, 0.26, 0.36]);
        let (f0, f1) = (uniform_flow(&g, 6.0), uniform_flow(&g, 10.0));
        let mut out = vec![0.0; g.len()];
        let at = |c1: bool, interval: usize, t: f64, out: &mut Vec<f32>| {
            let (a, b, f) = match interval {
                0 => (&fields[0], &fields[1], &f0),
                _ => (&fields[1], &fields[2], &f1),
            };
            match c1 {
                false => blend(&g, a, b, f, t, out),
                true => {
                    let (before, after) = match interval {
                        0 => (None, Some((&f1, 0.5))),
                        _ => (Some((&f0, 0.5)), None),
                    };
                    blend_c1(&g, a, b, f, before, after, t, out)
                }
            }
            out.clone()
        };
        for c1 in [false, true] {
            assert_eq!(at(c1, 0, 0.0, &mut out), fields[0]);
            assert_eq!(at(c1, 0, 1.0, &mut out), fields[1]);
        }
        // Slopes per unit t on either side of the middle slice, at samples well inside.
        let eps = 1e-3;
        let jump = |c1: bool, out: &mut Vec<f32>| {
            let left: Vec<f32> = at(c1, 0, 1.0 - eps, out);
            let right: Vec<f32> = at(c1, 1, eps, out);
            let k = 5 * g.nx + 30;
            let mid = fields[1][k] as f64;
            ((right[k] as f64 - mid) - (mid - left[k] as f64)) / eps
        };
        let (c0, smooth) = (jump(false, &mut out), jump(true, &mut out));
        // The warped blend's slope is the flow's: 6 cells, then 10.
        assert!((c0 - 4.0 * g.cell).abs() < 0.05 * g.cell, "{c0}");
        assert!(smooth.abs() < 0.01 * c0.abs(), "{smooth} against {c0}");
        let zero = Flow::zero(g.nx, g.ny);
        blend_c1(
            &g,
            &fields[1],
            &fields[1],
            &zero,
            Some((&zero, 0.5)),
            None,
            0.4,
            &mut out,
        );
        assert_eq!(out, fields[1]);
    }

    /// Slices unevenly spaced in z (a member passed through between two slices makes
    /// intervals of different lengths): a plane front moving 6 cells over an interval of
    /// length 1, then 20 over one of length 2, moves at 6 then 10 cells per unit of z. With
    /// the tangent the secant over both intervals the slope in z is continuous at the middle
    /// slice; the mean of the two flows, as on even slices, leaves a jump.
    #[test]
    fn the_c1_blend_scales_the_neighbours_flow_by_the_intervals_lengths() {
        let g = grid(80, 10);
        let fields = plane_fronts(&g, &[0.2, 0.26, 0.46]);
        let (f0, f1) = (uniform_flow(&g, 6.0), uniform_flow(&g, 20.0));
        let lengths = [1.0, 2.0];
        let jump = |ratios: bool| {
            let total = lengths[0] + lengths[1];
            let (r0, r1) = match ratios {
                true => (lengths[0] / total, lengths[1] / total),
                false => (0.5, 0.5),
            };
            let eps = 1e-3;
            let mut left = vec![0.0; g.len()];
            let mut right = vec![0.0; g.len()];
            blend_c1(
                &g,
                &fields[0],
                &fields[1],
                &f0,
                None,
                Some((&f1, r0)),
                1.0 - eps,
                &mut left,
            );
            blend_c1(
                &g,
                &fields[1],
                &fields[2],
                &f1,
                Some((&f0, r1)),
                None,
                eps,
                &mut right,
            );
            let k = 5 * g.nx + 30;
            let mid = fields[1][k] as f64;
            // Slopes per unit of z on either side.
            let below = (mid - left[k] as f64) / (eps * lengths[0]);
            let above = (right[k] as f64 - mid) / (eps * lengths[1]);
            above - below
        };
        let (even, scaled) = (jump(false), jump(true));
        // The mean of the two: tangents of 13 cells per unit of z below, 6.5 above.
        assert!((even.abs() - 6.5 * g.cell).abs() < 0.05 * g.cell, "{even}");
        assert!(scaled.abs() < 0.01 * even.abs(), "{scaled} against {even}");
    }

    #[test]
    fn a_translated_disc_is_registered_to_its_offset_and_met_half_way() {
        let g = grid(90, 60);
        let d = [3.4, 1.2]; // cells
        let (c, r) = ([0.4, 0.3], 0.12);
        let a = disc(&g, c, r, 4.0);
        let b = disc(&g, [c[0] + d[0] * g.cell, c[1] + d[1] * g.cell], r, 4.0);
        let f = register(&g, &a, &b, &WarpParams::default());
        let mid_c = [c[0] + 0.5 * d[0] * g.cell, c[1] + 0.5 * d[1] * g.cell];
        let truth = disc(&g, mid_c, r, 4.0);
        let m = mean_near_surface(&g, &truth, &f);
        assert!(
            (m[0] - d[0]).abs() < 0.1 && (m[1] - d[1]).abs() < 0.1,
            "mean flow at the surface {m:?}, offset {d:?}"
        );
        let mut warped = vec![0.0; g.len()];
        blend(&g, &a, &b, &f, 0.5, &mut warped);
        let e = off(&g, &warped, &truth);
        let lin = off(&g, &linear(&a, &b, 0.5), &truth);
        assert!(e.mean < 0.1 * g.cell, "warped {} m", e.mean);
        assert!(
            lin.mean > 2.0 * e.mean,
            "linear {} m, warped {} m",
            lin.mean,
            e.mean
        );
    }

    #[test]
    fn a_disc_moved_past_the_band_is_followed() {
        // 10 cells apart with a 4-cell band: the clamped fields' bands do not overlap, so only
        // the extension beyond the band gives the registration something to follow; linear
        // blending leaves two ghosts that vanish.
        let g = grid(100, 50);
        let (c, r) = ([0.3, 0.25], 0.08);
        let a = disc(&g, c, r, 4.0);
        let b = disc(&g, [c[0] + 0.10, c[1]], r, 4.0);
        let f = register(&g, &a, &b, &WarpParams::default());
        let mut warped = vec![0.0; g.len()];
        blend(&g, &a, &b, &f, 0.5, &mut warped);
        let truth = disc(&g, [c[0] + 0.05, c[1]], r, 4.0);
        let e = off(&g, &warped, &truth);
        assert!(e.mean < 0.25 * g.cell, "{} m", e.mean);
        assert!(e.area_rel.abs() < 0.02, "area off by {}", e.area_rel);
        let lin = off(&g, &linear(&a, &b, 0.5), &truth);
        assert!(lin.area_rel < -0.2, "linear area off by {}", lin.area_rel);
    }

    #[test]
    fn a_wave_profile_moved_along_the_tank_is_followed() {
        // A crest on still water, moved 3 cells along x: a slope, not a disc, so the
        // registration must carry the motion along the flat parts by smoothness.
        let g = grid(120, 40);
        let wave = |xc: f64| -> Vec<f32> {
            (0..g.len())
                .map(|k| {
                    let (x, y) = (g.x(k % g.nx), g.y(k / g.nx));
                    let eta = 0.12 + 0.1 * (-((x - xc) / 0.12f64).powi(2)).exp();
                    ((eta - y) * 0.8).clamp(-0.04, 0.04) as f32
                })
                .collect()
        };
        let (a, b, truth) = (wave(0.5), wave(0.56), wave(0.53));
        let f = register(&g, &a, &b, &WarpParams::default());
        let mut warped = vec![0.0; g.len()];
        blend(&g, &a, &b, &f, 0.5, &mut warped);
        let e = off(&g, &warped, &truth);
        let lin = off(&g, &linear(&a, &b, 0.5), &truth);
        assert!(
            e.max < 0.5 * lin.max,
            "warped {} m, linear {} m",
            e.max,
            lin.max
        );
    }
}
