//! The MPS weight function and the constants it induces on the initial square lattice
//! (Koshizuka & Oka 1996: number density n0 and the Laplacian's λ).

/// MPS weight `w(r) = re / r − 1` for `0 < r < re`, else 0 (Koshizuka & Oka 1996, eq. 3 of
/// docs/method.md uses the same kernel for gridding). The singular r = 0 is mapped to 0: two
/// particles never share a position while the collision model is active, and a 0 keeps a
/// degenerate pair harmless instead of infinite.
#[inline]
pub fn weight(r: f64, re: f64) -> f64 {
    if r > 0.0 && r < re { re / r - 1.0 } else { 0.0 }
}

/// Constants of an interior particle of the square lattice with spacing `l0`, for the radius
/// `re = re_over_l0 * l0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatticeConstants {
    /// Number density `n0 = Σ_j w(|r_j − r_i|)`.
    pub n0: f64,
    /// `λ = Σ_j |r_ij|² w_ij / Σ_j w_ij`, m² (the Laplacian model's variance correction).
    pub lambda: f64,
    /// Neighbours inside the radius.
    pub count: usize,
    /// `|Σ_j w_ij (r_j − r_i)/|r_ij||` for a particle on a flat free surface (neighbours only
    /// at or below its row): the reference of the asymmetry surface test.
    pub surface_asymmetry: f64,
}

/// Computes [`LatticeConstants`] by summing over the lattice offsets inside the radius.
pub fn lattice_constants(re_over_l0: f64, l0: f64) -> LatticeConstants {
    let re = re_over_l0 * l0;
    let k = re_over_l0.ceil() as i64;
    let (mut n0, mut r2w, mut count, mut fy) = (0.0, 0.0, 0, 0.0);
    for j in -k..=k {
        for i in -k..=k {
            if i == 0 && j == 0 {
                continue;
            }
            let (dx, dy) = (i as f64 * l0, j as f64 * l0);
            let r = (dx * dx + dy * dy).sqrt();
            let w = weight(r, re);
            if w > 0.0 {
                n0 += w;
                r2w += r * r * w;
                count += 1;
                if j <= 0 {
                    fy += w * dy / r;
                }
            }
        }
    }
    LatticeConstants {
        n0,
        lambda: r2w / n0,
        count,
        surface_asymmetry: fy.abs(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_lattice_reference_values() {
        // Reference values quoted for the square lattice (Koshizuka & Oka 1996 setting).
        let d = lattice_constants(2.1, 1.0);
        assert!((d.n0 - 6.5397).abs() < 5e-5, "n0(2.1) = {}", d.n0);
        assert_eq!(d.count, 12);
        let l = lattice_constants(3.1, 1.0);
        assert!((l.n0 - 18.9764).abs() < 5e-5, "n0(3.1) = {}", l.n0);
        assert!((l.lambda - 2.4485).abs() < 5e-5, "λ(3.1) = {}", l.lambda);
        assert_eq!(l.count, 28);
        // λ scales with l0², n0 does not depend on l0.
        let s = lattice_constants(3.1, 0.01);
        assert!((s.n0 - l.n0).abs() < 1e-9);
        assert!((s.lambda - l.lambda * 1e-4).abs() < 1e-12);
        // Surface particle at 2.1: 1.1 + 2 · 0.48492 / √2 · ... (hand sum) ≈ 1.836.
        assert!((d.surface_asymmetry - 1.8357).abs() < 1e-3);
    }

    #[test]
    fn weight_is_zero_outside_and_at_the_origin() {
        assert_eq!(weight(0.0, 2.0), 0.0);
        assert_eq!(weight(2.0, 2.0), 0.0);
        assert_eq!(weight(3.0, 2.0), 0.0);
        assert!((weight(1.0, 2.0) - 1.0).abs() < 1e-15);
    }
}
