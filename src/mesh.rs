//! Triangle meshes from the interpolated 3D distance field (METHOD.md §5).

use serde::{Deserialize, Serialize};

/// An indexed (welded) triangle mesh with per-vertex normals, counter-clockwise triangles seen
/// from outside the water. Coordinates: x travel, y up, z lateral.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    /// Vertex positions, 3 floats each.
    #[serde(with = "crate::codec::f32s")]
    pub positions: Vec<f32>,
    /// Unit outward normals, 3 floats per vertex.
    #[serde(with = "crate::codec::f32s")]
    pub normals: Vec<f32>,
    /// Triangle vertex indices, 3 per triangle.
    #[serde(with = "crate::codec::u32s")]
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len() / 3
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }
}
