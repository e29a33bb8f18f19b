//! Wavefront OBJ text for meshes: `v x y z`, `vn nx ny nz`, `f a//a b//b c//c` (1-based).
//!
//! Numbers are written in Rust's shortest round-trip form, so reading the file back gives the
//! same f32 values. A mesh without normals is written with `f a b c`.

use super::Mesh;
use std::fmt::Write;

/// Serialises `mesh` as OBJ text; `axes` says in the first comment what the coordinates are
/// ([`super::UpAxis::axes`]).
pub fn write(mesh: &Mesh, axes: &str) -> String {
    let (nv, nf) = (mesh.vertex_count(), mesh.triangle_count());
    let with_normals = mesh.normals.len() == mesh.positions.len() && nv > 0;
    let mut s = String::with_capacity(nv * 60 + nf * 30 + 100);
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "# wavedb water surface: {nv} vertices, {nf} triangles ({axes})"
    );
    for p in mesh.positions.chunks_exact(3) {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    if with_normals {
        for n in mesh.normals.chunks_exact(3) {
            let _ = writeln!(s, "vn {} {} {}", n[0], n[1], n[2]);
        }
    }
    for t in mesh.indices.chunks_exact(3) {
        let (a, b, c) = (t[0] + 1, t[1] + 1, t[2] + 1);
        if with_normals {
            let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
        } else {
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_values() {
        let mesh = Mesh {
            positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 1.0],
            normals: [0.0f32, 0.0, 1.0].repeat(4),
            indices: vec![0, 1, 2, 0, 2, 3],
        };
        let text = write(&mesh, "x travel, y up, z lateral");
        let count = |p: &str| text.lines().filter(|l| l.starts_with(p)).count();
        assert_eq!((count("v "), count("vn "), count("f ")), (4, 4, 2));
        assert!(text.contains("\nf 1//1 3//3 4//4\n"), "{text}");
        // Coordinates read back exactly.
        let third: Vec<f32> = text
            .lines()
            .filter(|l| l.starts_with("v "))
            .nth(2)
            .unwrap()
            .split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(third, vec![0.0, 1.0, 0.1]);
        let bare = write(
            &Mesh {
                normals: vec![],
                ..mesh
            },
            "axes",
        );
        assert!(bare.contains("\nf 1 2 3\n") && !bare.contains("vn"));
    }
}
