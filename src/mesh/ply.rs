//! Binary PLY (Stanford polygon format) for meshes: what Blender, Houdini and ParaView open.
//!
//! Written layout: `format binary_little_endian 1.0`, element `vertex` with float properties
//! `x y z nx ny nz`, element `face` with `property list uchar uint vertex_indices` (triangles).
//! The reader accepts binary little-endian files with any scalar vertex properties (it keeps
//! `x y z` and, when present, `nx ny nz`) and faces given as a list of any integer types;
//! polygons with more than three corners are split into fans.

use super::Mesh;

/// Why a PLY file could not be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlyError {
    /// The header is missing or malformed.
    #[error("malformed ply header: {0}")]
    Header(String),
    /// A format other than binary little-endian.
    #[error("unsupported ply format {0:?}: re-save the mesh as binary_little_endian 1.0")]
    Format(String),
    /// The body ends before all declared elements.
    #[error("ply body ends early: the file is truncated, write it again")]
    Truncated,
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index} but there are {vertices} vertices")]
    Index {
        /// Face number.
        face: usize,
        /// The offending index.
        index: u64,
        /// Vertex count.
        vertices: usize,
    },
}

/// Serialises `mesh` as binary little-endian PLY with per-vertex normals; `axes` says in the
/// header what the coordinates are ([`super::UpAxis::axes`]).
pub fn write_binary(mesh: &Mesh, axes: &str) -> Vec<u8> {
    let (nv, nf) = (mesh.vertex_count(), mesh.triangle_count());
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment wavedb water surface ({axes})\n\
         element vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         element face {nf}\nproperty list uchar uint vertex_indices\nend_header\n"
    );
    // Sized once and filled record by record: pushing value by value costs more than the
    // mesh's marching cubes take (this runs for every frame of every edit).
    let h = header.len();
    let mut out = vec![0u8; h + nv * 24 + nf * 13];
    out[..h].copy_from_slice(header.as_bytes());
    let (verts, faces) = out[h..].split_at_mut(nv * 24);
    let put = |dst: &mut [u8], src: &[f32]| {
        for (d, x) in dst.chunks_exact_mut(4).zip(src) {
            d.copy_from_slice(&x.to_le_bytes());
        }
    };
    for (v, rec) in verts.chunks_exact_mut(24).enumerate() {
        let (p, n) = rec.split_at_mut(12);
        put(p, &mesh.positions[3 * v..3 * v + 3]);
        // A mesh without normals gets zero normals.
        put(n, mesh.normals.get(3 * v..3 * v + 3).unwrap_or(&[0.0; 3]));
    }
    for (rec, t) in faces.chunks_exact_mut(13).zip(mesh.indices.chunks_exact(3)) {
        rec[0] = 3;
        for (d, i) in rec[1..].chunks_exact_mut(4).zip(t) {
            d.copy_from_slice(&i.to_le_bytes());
        }
    }
    out
}

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Result<Self, PlyError> {
        Ok(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            other => return Err(PlyError::Header(format!("unknown scalar type {other:?}"))),
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// Reads one value at the cursor as f64.
    fn read(self, r: &mut Reader) -> Result<f64, PlyError> {
        let b = r.take(self.size())?;
        Ok(match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b.try_into().expect("8 bytes")),
        })
    }
}

#[derive(Debug)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], PlyError> {
        let end = self.at.checked_add(n).ok_or(PlyError::Truncated)?;
        let s = self.bytes.get(self.at..end).ok_or(PlyError::Truncated)?;
        self.at = end;
        Ok(s)
    }
}

fn parse_header(bytes: &[u8]) -> Result<(Vec<Element>, usize), PlyError> {
    const END: &[u8] = b"end_header";
    let pos = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or_else(|| PlyError::Header("no end_header line".into()))?;
    let mut body = pos + END.len();
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) != Some(&b'\n') {
        return Err(PlyError::Header(
            "end_header is not followed by a newline".into(),
        ));
    }
    body += 1;
    let text = std::str::from_utf8(&bytes[..pos])
        .map_err(|_| PlyError::Header("header is not text".into()))?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(PlyError::Header(
            "the file does not start with \"ply\"".into(),
        ));
    }
    let mut elements: Vec<Element> = Vec::new();
    let mut format_seen = false;
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, v] => {
                if *f != "binary_little_endian" || *v != "1.0" {
                    return Err(PlyError::Format(format!("{f} {v}")));
                }
                format_seen = true;
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| PlyError::Header(format!("bad element count {count:?}")))?,
                properties: Vec::new(),
            }),
            ["property", "list", n, t, name] => elements
                .last_mut()
                .ok_or_else(|| PlyError::Header("property before any element".into()))?
                .properties
                .push(Property::List(
                    name.to_string(),
                    Scalar::parse(n)?,
                    Scalar::parse(t)?,
                )),
            ["property", t, name] => elements
                .last_mut()
                .ok_or_else(|| PlyError::Header("property before any element".into()))?
                .properties
                .push(Property::Scalar(name.to_string(), Scalar::parse(t)?)),
            _ => return Err(PlyError::Header(format!("unexpected line {line:?}"))),
        }
    }
    if !format_seen {
        return Err(PlyError::Header("no format line".into()));
    }
    Ok((elements, body))
}

/// Parses a binary little-endian PLY file into a triangle mesh. Without normals in the file,
/// `normals` is left empty.
pub fn read(bytes: &[u8]) -> Result<Mesh, PlyError> {
    let (elements, body) = parse_header(bytes)?;
    let mut r = Reader { bytes, at: body };
    let mut mesh = Mesh::default();
    let mut has_normals = false;
    for el in &elements {
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        if is_vertex {
            let names: Vec<&str> = el
                .properties
                .iter()
                .map(|p| match p {
                    Property::Scalar(n, _) | Property::List(n, _, _) => n.as_str(),
                })
                .collect();
            for need in ["x", "y", "z"] {
                if !names.contains(&need) {
                    return Err(PlyError::Header(format!("vertex has no property {need}")));
                }
            }
            has_normals = ["nx", "ny", "nz"].iter().all(|n| names.contains(n));
            // Bound the allocation by what the body can hold (a hostile count must not abort).
            let cap = el.count.min(bytes.len() / 3);
            mesh.positions.reserve(cap * 3);
        }
        for _ in 0..el.count {
            let mut p = [0.0f32; 3];
            let mut nrm = [0.0f32; 3];
            for prop in &el.properties {
                match prop {
                    Property::Scalar(name, t) => {
                        let v = t.read(&mut r)? as f32;
                        if is_vertex {
                            match name.as_str() {
                                "x" => p[0] = v,
                                "y" => p[1] = v,
                                "z" => p[2] = v,
                                "nx" => nrm[0] = v,
                                "ny" => nrm[1] = v,
                                "nz" => nrm[2] = v,
                                _ => {}
                            }
                        }
                    }
                    Property::List(name, nt, it) => {
                        let n = nt.read(&mut r)?;
                        if !(n >= 0.0 && n.fract() == 0.0) {
                            return Err(PlyError::Header(format!("bad list length {n}")));
                        }
                        let n = n as usize;
                        let wanted =
                            is_face && (name == "vertex_indices" || name == "vertex_index");
                        if !wanted {
                            r.take(n.checked_mul(it.size()).ok_or(PlyError::Truncated)?)?;
                            continue;
                        }
                        let mut poly = Vec::with_capacity(n.min(64));
                        for _ in 0..n {
                            let v = it.read(&mut r)?;
                            if !(v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64) {
                                return Err(PlyError::Header(format!("bad vertex index {v}")));
                            }
                            poly.push(v as u32);
                        }
                        for w in 1..poly.len().saturating_sub(1) {
                            mesh.indices
                                .extend_from_slice(&[poly[0], poly[w], poly[w + 1]]);
                        }
                    }
                }
            }
            if is_vertex {
                mesh.positions.extend_from_slice(&p);
                if has_normals {
                    mesh.normals.extend_from_slice(&nrm);
                }
            }
        }
    }
    let nv = mesh.vertex_count();
    if let Some((at, &i)) = mesh
        .indices
        .iter()
        .enumerate()
        .find(|&(_, &i)| i as usize >= nv)
    {
        return Err(PlyError::Index {
            face: at / 3,
            index: i as u64,
            vertices: nv,
        });
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::marching_cubes::marching_cubes;

    fn sphere_mesh() -> Mesh {
        let h = 1.0 / 16.0;
        let f = move |i: usize, j: usize, k: usize| {
            let p = [i, j, k].map(|x| x as f64 * h - 0.5);
            (0.3 - (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()) as f32
        };
        marching_cubes([17; 3], [-0.5; 3], [h; 3], &f, true)
    }

    #[test]
    fn write_then_read_is_identity() {
        let m = sphere_mesh();
        assert!(m.triangle_count() > 100);
        let bytes = write_binary(&m, crate::mesh::UpAxis::Y.axes());
        let back = read(&bytes).unwrap();
        assert_eq!(back, m);
        let header = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        assert_eq!(
            bytes.len(),
            header + 24 * m.vertex_count() + 13 * m.triangle_count()
        );
        let text = std::str::from_utf8(&bytes[..header]).unwrap();
        assert!(text.contains(&format!("element face {}", m.triangle_count())));
        // Empty meshes round-trip too.
        assert_eq!(
            read(&write_binary(
                &Mesh::default(),
                crate::mesh::UpAxis::Y.axes()
            ))
            .unwrap(),
            Mesh::default()
        );
    }

    #[test]
    fn bad_files_are_errors_not_panics() {
        let bytes = write_binary(&sphere_mesh(), crate::mesh::UpAxis::Y.axes());
        assert_eq!(read(&bytes[..bytes.len() - 5]), Err(PlyError::Truncated));
        assert!(matches!(read(b"hello"), Err(PlyError::Header(_))));
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n";
        assert!(matches!(read(ascii), Err(PlyError::Format(_))));
        let huge = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000000\n\
                     property float x\nproperty float y\nproperty float z\nend_header\n";
        assert_eq!(read(huge), Err(PlyError::Truncated));
        // A quad with an index past the vertex count.
        let mut quad = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n\
            property float x\nproperty float y\nproperty float z\n\
            element face 1\nproperty list uchar int vertex_indices\nend_header\n"
            .to_vec();
        quad.extend_from_slice(&[0; 12]);
        quad.push(4);
        for i in [0i32, 0, 0, 7] {
            quad.extend_from_slice(&i.to_le_bytes());
        }
        assert!(matches!(read(&quad), Err(PlyError::Index { index: 7, .. })));
    }
}
