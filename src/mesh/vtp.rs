//! A mesh as VTK XML PolyData (`.vtp`): the files a ParaView collection (`meshes.pvd`) lists,
//! since ParaView's collection reader opens VTK XML data sets only. Points, per-point
//! `Normals` and triangles as polygons, in binary ([`crate::vtk`]).

use super::Mesh;
use crate::vtk::{Doc, Values};

/// The `.vtp` file of `mesh`.
pub fn write(mesh: &Mesh) -> Vec<u8> {
    let (nv, nt) = (mesh.vertex_count(), mesh.triangle_count());
    let mut doc = Doc::new();
    let normals = if mesh.normals.len() == mesh.positions.len() {
        format!(
            "<PointData Normals=\"Normals\">\n{}\n</PointData>\n",
            doc.array(Some("Normals"), 3, Values::F32(&mesh.normals))
        )
    } else {
        String::new()
    };
    let points = doc.array(None, 3, Values::F32(&mesh.positions));
    // Vertex counts stay far below 2³¹ (a frame's grid holds at most a few million cells).
    let connectivity: Vec<i32> = mesh.indices.iter().map(|&i| i as i32).collect();
    let offsets: Vec<i32> = (1..=nt).map(|t| 3 * t as i32).collect();
    let conn = doc.array(Some("connectivity"), 1, Values::I32(&connectivity));
    let offs = doc.array(Some("offsets"), 1, Values::I32(&offsets));
    let body = format!(
        "<PolyData>\n<Piece NumberOfPoints=\"{nv}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" \
         NumberOfStrips=\"0\" NumberOfPolys=\"{nt}\">\n{normals}<Points>\n{points}\n</Points>\n\
         <Polys>\n{conn}\n{offs}\n</Polys>\n</Piece>\n</PolyData>\n"
    );
    doc.finish("PolyData", &body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declares_its_counts_and_every_array() {
        let m = Mesh {
            positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            normals: [0.0f32, 0.0, 1.0].repeat(4),
            indices: vec![0, 2, 1, 0, 1, 3],
        };
        let file = write(&m);
        let head = String::from_utf8_lossy(&file[..file.len().min(1200)]).into_owned();
        assert!(head.contains("NumberOfPoints=\"4\""), "{head}");
        assert!(head.contains("NumberOfPolys=\"2\""), "{head}");
        for name in ["Normals", "connectivity", "offsets"] {
            assert!(head.contains(&format!("Name=\"{name}\"")), "{name}: {head}");
        }
        assert!(head.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\""));
        // Without normals the file has no point data.
        let bare = Mesh {
            normals: vec![],
            ..m
        };
        assert!(!String::from_utf8_lossy(&write(&bare)).contains("PointData"));
    }
}
