//! Initial particles: the square lattice, the solid mask (tank walls and obstacle polygons),
//! wall and dummy layers, and the fluid sites.
//!
//! Site (i, j) has its centre at `((i + ½) l0, (j + ½) l0)`; the tank interior is
//! `0 ≤ i < nx, 0 ≤ j < ny`. A solid site's layer is its Chebyshev lattice distance to the
//! nearest open (non-solid, inside the tank) site. Layers `1..=wall_layers` become wall
//! particles (they solve the PPE), the next `dummy_layers` become dummy particles (number
//! density only), deeper solid sites are dropped: walls get exactly the layers their
//! neighbourhoods reach, and nothing exists outside the tank's walls.

use super::scene::Scene;

/// Particle kinds as stored in [`crate::mps::BoundaryParticles::kind`].
pub const KIND_WALL: u8 = 1;
/// Dummy particle kind.
pub const KIND_DUMMY: u8 = 2;

/// Generated initial particles.
pub(crate) struct Initial {
    /// Tank cells along x and y.
    pub nx: usize,
    pub ny: usize,
    /// Dummy particles first, then walls.
    pub boundary: Vec<[f64; 2]>,
    pub n_dummy: usize,
    /// Fluid particle positions, row-major lattice order.
    pub fluid: Vec<[f64; 2]>,
}

/// Tank size in lattice cells (rounded, at least 4).
pub(crate) fn tank_cells(scene: &Scene) -> (usize, usize) {
    let nx = (scene.tank.length / scene.l0).round().max(4.0) as usize;
    let ny = (scene.tank.height / scene.l0).round().max(4.0) as usize;
    (nx, ny)
}

/// The water column as released (width, height), m: the lattice sites whose centres
/// `(k + ½) l0` lie inside the declared column and the tank, times l0 (what [`build`] fills
/// with the column's fluid, obstacles aside).
pub(crate) fn released_column(scene: &Scene) -> [f64; 2] {
    let (nx, ny) = tank_cells(scene);
    let l0 = scene.l0;
    // Sites k in 0..n with (k + ½) l0 < extent: the closed form, corrected for rounding.
    let sites = |extent: f64, n: usize| {
        let n = n as f64;
        let mut k = (extent / l0 - 0.5).ceil().clamp(0.0, n);
        while k > 0.0 && (k - 0.5) * l0 >= extent {
            k -= 1.0;
        }
        while k < n && (k + 0.5) * l0 < extent {
            k += 1.0;
        }
        k
    };
    [
        sites(scene.column.width, nx) * l0,
        sites(scene.column.height, ny) * l0,
    ]
}

/// Even-odd point-in-polygon test.
fn inside_polygon(p: [f64; 2], poly: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for k in 0..n {
        let a = poly[k];
        let b = poly[(k + 1) % n];
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn in_obstacle(scene: &Scene, c: [f64; 2]) -> bool {
    scene.walls.iter().any(|w| inside_polygon(c, &w.points))
}

fn is_fluid_site(scene: &Scene, c: [f64; 2]) -> bool {
    let col = c[0] < scene.column.width && c[1] < scene.column.height;
    let still = c[1] < scene.still_water.depth;
    let block = scene
        .blocks
        .iter()
        .any(|b| c[0] >= b.x0 && c[0] < b.x1 && c[1] >= b.y0 && c[1] < b.y1);
    (col || still || block) && !in_obstacle(scene, c)
}

/// Number of fluid particles the scene starts with (for validation).
pub(crate) fn fluid_count(scene: &Scene) -> usize {
    let (nx, ny) = tank_cells(scene);
    let l0 = scene.l0;
    let mut n = 0;
    for j in 0..ny {
        for i in 0..nx {
            let c = [(i as f64 + 0.5) * l0, (j as f64 + 0.5) * l0];
            if is_fluid_site(scene, c) {
                n += 1;
            }
        }
    }
    n
}

/// Builds the initial particles of a validated scene.
pub(crate) fn build(scene: &Scene) -> Initial {
    let l0 = scene.l0;
    let (nx, ny) = tank_cells(scene);
    let wl = scene.solver.wall_layers as i64;
    let layers = wl + scene.solver.dummy_layers() as i64;
    let (nxi, nyi) = (nx as i64, ny as i64);
    // Lattice window: `layers` sites beyond the side walls and the floor, up to the rim.
    let w = (nxi + 2 * layers) as usize;
    let h = (nyi + layers) as usize;
    let centre = |i: i64, j: i64| [(i as f64 + 0.5) * l0, (j as f64 + 0.5) * l0];
    let at = |i: i64, j: i64| ((i + layers) as usize) + ((j + layers) as usize) * w;
    // 0 = open, u8::MAX = solid with unknown layer.
    let mut dist = vec![u8::MAX; w * h];
    for j in -layers..nyi {
        for i in -layers..nxi + layers {
            let inside = i >= 0 && i < nxi && j >= 0;
            if inside && !in_obstacle(scene, centre(i, j)) {
                dist[at(i, j)] = 0;
            }
        }
    }
    // Multi-source breadth-first layers, 8-connected, up to `layers` deep.
    for d in 1..=layers as u8 {
        let prev = dist.clone();
        for j in -layers..nyi {
            for i in -layers..nxi + layers {
                if prev[at(i, j)] != u8::MAX {
                    continue;
                }
                let mut near = false;
                for dj in -1..=1 {
                    for di in -1..=1 {
                        let (a, b) = (i + di, j + dj);
                        if a >= -layers && a < nxi + layers && b >= -layers && b < nyi {
                            near |= prev[at(a, b)] == d - 1;
                        }
                    }
                }
                if near {
                    dist[at(i, j)] = d;
                }
            }
        }
    }
    let (mut dummy, mut wall, mut fluid) = (Vec::new(), Vec::new(), Vec::new());
    for j in -layers..nyi {
        for i in -layers..nxi + layers {
            let d = dist[at(i, j)] as i64;
            let c = centre(i, j);
            if d == 0 {
                if is_fluid_site(scene, c) {
                    fluid.push(c);
                }
            } else if d <= wl {
                wall.push(c);
            } else if d <= layers {
                dummy.push(c);
            }
        }
    }
    if let Some(p) = &scene.perturb {
        perturb(&mut fluid, p, l0);
    }
    let n_dummy = dummy.len();
    dummy.extend(wall);
    Initial {
        nx,
        ny,
        boundary: dummy,
        n_dummy,
        fluid,
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): one well-mixed 64-bit value per input.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform value in [-1, 1) from 53 bits of `bits`.
fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Moves each fluid particle by its own offset, drawn from the seed and its index only.
fn perturb(fluid: &mut [[f64; 2]], p: &super::scene::Perturb, l0: f64) {
    let a = p.amplitude * l0;
    let base = splitmix64(p.seed);
    for (k, c) in fluid.iter_mut().enumerate() {
        let r = splitmix64(base ^ (2 * k as u64));
        let s = splitmix64(base ^ (2 * k as u64 + 1));
        c[0] += a * unit(r);
        c[1] += a * unit(s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mps::scene::Wall;

    #[test]
    fn a_perturbation_moves_fluid_only_within_its_amplitude_and_repeats_with_its_seed() {
        let plain = Scene::default();
        let mut moved = plain.clone();
        moved.perturb = Some(crate::mps::scene::Perturb {
            amplitude: 0.01,
            seed: 7,
        });
        let (a, b) = (build(&plain), build(&moved));
        assert_eq!(a.boundary, b.boundary, "walls stay on the lattice");
        assert_eq!(a.fluid.len(), b.fluid.len());
        let bound = 0.01 * plain.l0;
        let mut largest = 0.0f64;
        for (p, q) in a.fluid.iter().zip(&b.fluid) {
            for d in 0..2 {
                let off = (q[d] - p[d]).abs();
                assert!(off <= bound, "{off} > {bound}");
                largest = largest.max(off);
            }
        }
        // The offsets fill their range and differ between particles.
        assert!(largest > 0.9 * bound, "{largest}");
        assert_ne!(b.fluid[0][0] - a.fluid[0][0], b.fluid[1][0] - a.fluid[1][0]);
        assert_eq!(
            build(&moved).fluid,
            b.fluid,
            "the same seed, the same particles"
        );
        moved.perturb.as_mut().unwrap().seed = 8;
        assert_ne!(
            build(&moved).fluid,
            b.fluid,
            "another seed, other particles"
        );
        // The mean offset is near 0 (about 1,800 particles: within a few standard errors).
        let mean: f64 = a
            .fluid
            .iter()
            .zip(&b.fluid)
            .map(|(p, q)| q[0] - p[0])
            .sum::<f64>()
            / a.fluid.len() as f64;
        assert!(mean.abs() < 0.1 * bound, "{mean}");
    }

    #[test]
    fn tank_walls_have_the_needed_layers() {
        let mut s = Scene::default();
        s.tank.length = 0.1;
        s.tank.height = 0.08;
        s.column.width = 0.05;
        s.column.height = 0.05;
        s.still_water.depth = 0.0;
        let init = build(&s);
        assert_eq!((init.nx, init.ny), (10, 8));
        assert_eq!(init.fluid.len(), 25);
        // 1 wall + 3 dummy layers: floor 4 × 18 wide, two sides 4 × 8 high.
        let nwall = init.boundary.len() - init.n_dummy;
        assert_eq!(init.boundary.len(), 4 * 18 + 2 * 4 * 8);
        assert_eq!(nwall, 12 + 2 * 8);
        // Walls sit half a spacing outside the interior.
        let l0 = s.l0;
        for p in &init.boundary[init.n_dummy..] {
            let on_left = (p[0] + 0.5 * l0).abs() < 1e-12;
            let on_right = (p[0] - 0.105).abs() < 1e-12;
            let on_floor = (p[1] + 0.5 * l0).abs() < 1e-12;
            assert!(on_left || on_right || on_floor, "{p:?}");
        }
    }

    #[test]
    fn obstacle_polygons_become_solid() {
        let mut s = Scene::default();
        s.walls.push(Wall {
            points: vec![[0.8, 0.0], [1.6, 0.0], [1.6, 0.2]],
        });
        let plain = build(&Scene::default());
        let init = build(&s);
        assert!(init.fluid.len() < plain.fluid.len());
        for p in &init.fluid {
            assert!(!inside_polygon(*p, &s.walls[0].points));
        }
        // The slope's surface carries wall particles (above the floor, inside the tank).
        let on_slope = init.boundary[init.n_dummy..]
            .iter()
            .filter(|p| p[0] > 0.9 && p[0] < 1.5 && p[1] > 0.02)
            .count();
        assert!(on_slope >= 50, "{on_slope} wall particles on the slope");
        assert_eq!(fluid_count(&s), init.fluid.len());
    }
}
